//! `pofd certs`: a development CA and certificates, in the layout `--tls DIR` reads; and
//! `pofd token`: a bearer token file.

use std::path::PathBuf;

#[derive(clap::Args)]
pub struct CertsArgs {
    /// The directory to write: ca.crt, tls.crt, tls.key (the key readable by its owner only).
    #[arg(long)]
    out: PathBuf,
    /// The CA's directory (ca.crt, ca.key); a new CA is made there when it has none
    /// (default: OUT/ca). Issue every process's certificate from the same CA.
    #[arg(long)]
    ca: Option<PathBuf>,
    /// A DNS name or IP address the certificate is valid for (repeat); localhost,
    /// 127.0.0.1 and ::1 are always included.
    #[arg(long = "host")]
    hosts: Vec<String>,
    /// The certificate's common name.
    #[arg(long, default_value = "pofd")]
    name: String,
    /// Days the certificate is valid.
    #[arg(long, default_value_t = 365, value_parser = clap::value_parser!(u32).range(1..=3650))]
    days: u32,
}

pub fn run(args: &CertsArgs) -> anyhow::Result<()> {
    let ca_dir = args.ca.clone().unwrap_or_else(|| args.out.join("ca"));
    let issued = pofd_proto::tls::issue(&pofd_proto::tls::Issue {
        ca_dir: &ca_dir,
        out: &args.out,
        name: &args.name,
        hosts: &args.hosts,
        days: args.days,
    })?;
    if issued.new_ca {
        println!(
            "made a CA in {} (keep ca.key private; issue more certificates with --ca {})",
            ca_dir.display(),
            ca_dir.display()
        );
    }
    println!(
        "wrote {} (ca.crt, tls.crt, tls.key) for {}, valid {} days: pass it as --tls {}",
        args.out.display(),
        issued.hosts.join(", "),
        args.days,
        args.out.display()
    );
    Ok(())
}

#[derive(clap::Args)]
pub struct TokenArgs {
    /// The token file to make (readable by its owner only); one already there is kept.
    file: PathBuf,
}

pub fn token(args: &TokenArgs) -> anyhow::Result<()> {
    let existed = args.file.exists();
    crate::secure::ensure_token_file(&args.file)?;
    println!(
        "{} {}: pass it as --token-file (and --actor-token-file, --store-token-file)",
        if existed { "kept" } else { "wrote" },
        args.file.display()
    );
    Ok(())
}
